"""Issue 11's reach: the default mission through stock PX4 behaviour, measured.

Flies `aerotool fly` (two processes, MAVLink over UDP) on variants of mission/wall.toml and reads
each log: outcome, true-force RMS (the contact force along the surface normal from /truth, against
f_d, after the ramp) and the sensor's, tangential RMS |q_l - q_d| (force phase, after the ramp),
max tilt. Variants: PX4 rate loop at 100 Hz and 50 Hz ODOMETRY in lockstep; PX4's stock rate
gains; THR_MDL_FAC 0 on motors of curve 0.3; the paper's rate loop for comparison; in real time
(speed 1) with no added latency, 2 ms +- 1 ms and 5 ms +- 1 ms each way, and lockstep with
2 +- 1 ms (docs/px4_control.md 3-4); with --paper, every mission of mission/paper/ with its rate
loop switched to PX4's (docs/paper.md's PX4 column). Real-time rows depend on the machine's load.

    python benchmarks/px4_reach.py [--quick] [--paper] [--only NAME ...] [--json FILE]

Numbers, not a test: tests/system/test_px4_mission.py flies the short versions in CI.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aerotool.runlog.log import read_log  # noqa: E402

STOCK_GAINS = {"MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003,
               "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003,
               "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAW_TQ_CUTOFF": 2.0}


def mission_text(base: Path, sections: dict) -> str:
    """base's TOML with keys set per section (a key replaced where it is, else appended)."""
    text = base.read_text()
    for sec, keys in sections.items():
        m = re.search(rf"^\[{sec}\]\s*$", text, re.M)
        if m is None:
            text += f"\n[{sec}]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in keys.items())
            continue
        start = m.end()
        nxt = re.search(r"^\[", text[start:], re.M)
        end = start + nxt.start() if nxt else len(text)
        body = text[start:end]
        for k, v in keys.items():
            line = f"{k} = {_toml(v)}"
            if re.search(rf"^{k}\s*=.*$", body, re.M):
                body = re.sub(rf"^{k}\s*=.*$", line, body, count=1, flags=re.M)
            else:
                body = body.rstrip("\n") + "\n" + line + "\n\n"
        text = text[:start] + body + text[end:]
    return text


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def fly(text: str, workdir: Path, name: str, extra=()) -> dict:
    mfile = workdir / f"{name}.toml"
    mfile.write_text(text)
    log = workdir / f"{name}.mcap"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "fly", str(mfile), "--quiet",
                        "--log", str(log), *extra], cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    out = {"name": name, "exit": r.returncode, "wall_s": round(wall, 1)}
    out.update(metrics(log))
    if r.returncode != 0:
        out["line"] = (r.stderr.strip().splitlines() or [""])[-1]
    return out


def metrics(log: Path) -> dict:
    status = [m.message for m in read_log(log, topics=["/offboard/status"])]
    truth = {m.t_ns // 1000: m.message for m in read_log(log, topics=["/truth"])}
    events = [m.message for m in read_log(log, topics=["/events"])]
    outcome = next((e["message"] for e in events if e["name"] == "outcome"), None)
    force = [s for s in status if s["phase"] == "force" and s["law"] == "force"]
    res = {"outcome": outcome}
    q = [tr["quaternion_wxyz"] for tr in truth.values()]
    res["max_tilt_deg"] = round(max(math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))
                                    for _, x, y, _ in q), 1) if q else None
    if not force:
        return res
    t_ramp = force[0]["t_s"] + 1.5          # after the 1 s ramp, as review's bar
    f_d = force[-1]["force_desired_n"]
    sens, tan, true = [], [], []
    for s in force:
        if s["t_s"] < t_ramp:
            continue
        sens.append(s["force_normal_n"] - s["force_desired_n"])
        tan.append(math.hypot(s["q_l_m"][0] - s["q_d_m"][0], s["q_l_m"][1] - s["q_d_m"][1]))
    for t_us, tr in truth.items():
        if t_us * 1e-6 < t_ramp or t_us * 1e-6 > force[-1]["t_s"]:
            continue
        n, f = tr["surface_normal_ned"], tr["contact_force_ned_n"]
        true.append(n[0] * f[0] + n[1] * f[1] + n[2] * f[2] - f_d)

    def rms(v):
        return math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")

    res.update({"force_sensor_rms_pct": round(100 * rms(sens) / f_d, 2),
                "force_true_rms_pct": round(100 * rms(true) / f_d, 2),
                "tangential_rms_mm": round(1e3 * rms(tan), 2)})
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="lockstep variants only")
    ap.add_argument("--paper", action="store_true", help="also the missions of mission/paper/")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--only", nargs="+", metavar="NAME",
                    help="fly only these variants (by name; see the rows of a full run)")
    a = ap.parse_args(argv)
    wall = ROOT / "mission" / "wall.toml"
    rows = []
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        variants = [
            ("px4-100Hz", {}, ()),
            ("px4-50Hz", {"controller": {"telemetry_rate_hz": 50.0}}, ()),
            ("px4-100Hz-stock-gains", {"px4": STOCK_GAINS}, ()),
            # PX4's default THR_MDL_FAC = 0 on motors of curve 0.3, MPC_THR_HOVER measured for it
            ("px4-100Hz-THR_MDL_FAC-0", {"px4": {"THR_MDL_FAC": 0.0, "MPC_THR_HOVER": 0.4837}},
             ()),
            ("paper-loop-250Hz", {"plant": {"rate_controller": "paper", "ekf_rate_hz": 250.0},
                                  "controller": {"telemetry_rate_hz": 250.0},
                                  "vehicle": {"max_thrust_n": 30.0}, "px4": {"MPC_THR_HOVER": 0.49}},
             ()),
        ]
        if not a.quick:
            rt = ("--realtime", "--speed", "1")
            variants += [
                ("px4-100Hz-realtime-0ms", {}, rt),
                # latency L + U(0, J) each way: 2 +- 1 ms is L 1 ms, J 2 ms; 5 +- 1 ms is 4 + 2
                ("px4-100Hz-realtime-2+-1ms",
                 {"link": {"latency_s": 0.001, "jitter_s": 0.002, "seed": 7}}, rt),
                ("px4-100Hz-realtime-5+-1ms",
                 {"link": {"latency_s": 0.004, "jitter_s": 0.002, "seed": 7}}, rt),
                ("px4-100Hz-lockstep-2+-1ms",
                 {"link": {"latency_s": 0.001, "jitter_s": 0.002, "seed": 7}}, ()),
            ]
        if a.only:
            variants = [v for v in variants if v[0] in a.only]
        for name, sections, extra in variants:
            rows.append(fly(mission_text(wall, sections), d, name, extra))
            print(json.dumps(rows[-1]), flush=True)
        if a.paper:
            for f in sorted((ROOT / "mission" / "paper").glob("*.toml")):
                for loop in ("paper", "px4"):
                    sec = {"plant": {"rate_controller": loop}}
                    if loop == "px4":
                        sec["plant"]["ekf_rate_hz"] = 100.0
                        sec["controller"] = {"telemetry_rate_hz": 100.0}
                        sec["vehicle"] = {"max_thrust_n": 36.0}
                        sec["px4"] = {"MPC_THR_HOVER": 0.409}
                    rows.append(fly(mission_text(f, sec), d, f"{f.stem}-{loop}"))
                    print(json.dumps(rows[-1]), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
