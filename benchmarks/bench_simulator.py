"""`aerotool plant --autopilot px4` against the scripted PX4 stand-in (tests/px4_standin.py) in
another process: lockstep real-time factor (wall) and the plant's own CPU per simulated second
(os.wait4's rusage: fair on a loaded machine). Prints numbers, asserts nothing.

    .venv/bin/python benchmarks/bench_simulator.py [--seconds 20] [--no-log] [--instance N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    ap.add_argument("--no-log", action="store_true", help="run the plant without --log")
    ap.add_argument("--instance", type=int, default=41)
    a = ap.parse_args()
    from px4_standin import StandIn

    from aerotool.mission import airframe as AF
    from aerotool.mission.model import parse_mission

    text = '[plant]\nstart = "hover"\nstart_position_ned_m = [0.0, 0.0, -2.0]\n'
    m = parse_mission(text)
    x = AF.thrust_curve_inverse(AF.hover_thrust(m.vehicle, m.px4.THR_MDL_FAC), m.px4.THR_MDL_FAC)
    with tempfile.TemporaryDirectory() as d:
        mission = Path(d) / "hover.toml"
        mission.write_text(text)
        cmd = [sys.executable, "-m", "aerotool.cli", "plant", str(mission), "--autopilot", "px4",
               "--instance", str(a.instance), "--quiet"]
        if not a.no_log:
            cmd += ["--log", str(Path(d) / "plant.mcap")]
        p = subprocess.Popen(cmd, cwd=ROOT)
        s = StandIn(4560 + a.instance)
        s.fly(lambda t: (True, (x,) * 4), 1_000_000, timeout_s=120)      # warm-up
        t0 = time.monotonic()
        s.fly(lambda t: (True, (x,) * 4), int((1.0 + a.seconds) * 1e6), timeout_s=600)
        wall = time.monotonic() - t0
        s.close()
        _, status, ru = os.wait4(p.pid, 0)
    cpu = ru.ru_utime + ru.ru_stime
    print(f"lockstep {a.seconds:g} s simulated (250 Hz, {'no log' if a.no_log else 'full log'}):"
          f" wall {wall:.2f} s, RTF {a.seconds / wall:.2f}")
    print(f"plant CPU (whole process incl. start-up) {cpu:.2f} s = "
          f"{cpu / (1.0 + a.seconds) * 1e3:.0f} ms per simulated s, "
          f"{cpu / ((1.0 + a.seconds) * 250) * 1e6:.0f} us per IMU period")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
